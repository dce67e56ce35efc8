#include "hilumi/config/yaml.h"

#include <string>

#include "hilumi/base/file_util.h"

namespace hilumi::config {

Result<YAML::Node> LoadString(const std::string& text, const std::string& name) {
  try {
    return YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    return InvalidArgumentError(name + ": not valid YAML at line " +
                                std::to_string(e.mark.line + 1) + ": " + e.msg);
  } catch (const YAML::Exception& e) {
    return InvalidArgumentError(name + ": " + e.what());
  }
}

Result<YAML::Node> LoadFile(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(std::string text, ReadFileBytes(path, 1 << 20));
  return LoadString(text, path);
}

std::string FieldName(const YAML::Node& parent, const std::string& where, const std::string& key) {
  std::string name = where.empty() ? key : where + "." + key;
  const YAML::Node value = parent[key];
  if (value && value.Mark().line >= 0)
    name += " (line " + std::to_string(value.Mark().line + 1) + ")";
  return name;
}

Status OnlyKeys(const YAML::Node& node, const std::string& where,
                std::initializer_list<const char*> allowed) {
  if (!node || node.IsNull()) return Status::Ok();
  if (!node.IsMap()) return InvalidArgumentError(where + " must be a map of key: value");
  for (const auto& entry : node) {
    const std::string key = entry.first.as<std::string>();
    bool known = false;
    for (const char* a : allowed) known = known || key == a;
    if (known) continue;
    std::string list;
    for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
    return InvalidArgumentError(where + ": unknown key '" + key + "' at line " +
                                std::to_string(entry.first.Mark().line + 1) + " (known: " + list +
                                ")");
  }
  return Status::Ok();
}

}  // namespace hilumi::config
