# Writes hilumi/msg/message_traits.h from the IDL files: the DDS type name of
# every struct and an X-macro over all of them. Run with cmake -P.
# Inputs: IDL_FILES (list), OUT (header path).
set(body "")
set(list_macro "")
foreach(idl ${IDL_FILES})
  file(READ ${idl} text)
  # Strip comments so commented-out structs are not picked up.
  string(REGEX REPLACE "//[^\n]*" "" text "${text}")
  if(NOT text MATCHES "module[ \t\n]+hilumi[ \t\n]*{[ \t\n]*module[ \t\n]+msg")
    message(FATAL_ERROR "${idl}: expected every type inside 'module hilumi { module msg {'")
  endif()
  string(REGEX MATCHALL "struct[ \t\n]+[A-Za-z_][A-Za-z0-9_]*[ \t\n]*{" decls "${text}")
  foreach(decl ${decls})
    string(REGEX REPLACE "struct[ \t\n]+([A-Za-z_][A-Za-z0-9_]*).*" "\\1" name "${decl}")
    string(APPEND body "template <>\nstruct MessageTraits<${name}> {\n"
                       "  static constexpr const char* kTypeName = \"hilumi::msg::${name}\";\n"
                       "  static constexpr const char* kShortName = \"${name}\";\n};\n\n")
    string(APPEND list_macro " \\\n  X(${name})")
  endforeach()
endforeach()
file(WRITE ${OUT}.tmp
"// Generated from idl/ by cmake/GenerateMessageTraits.cmake. Do not edit.\n"
"#ifndef HILUMI_MSG_MESSAGE_TRAITS_H_\n#define HILUMI_MSG_MESSAGE_TRAITS_H_\n\n"
"#include \"hilumi/common.h\"\n#include \"hilumi/coordination.h\"\n"
"#include \"hilumi/inference.h\"\n#include \"hilumi/status.h\"\n\n"
"namespace hilumi::msg {\n\n"
"// Compile-time facts about one IDL struct.\ntemplate <typename T>\nstruct MessageTraits;\n\n"
"${body}"
"// X(Type) for every IDL struct, in IDL order.\n#define HILUMI_MSG_FOR_EACH_STRUCT(X)${list_macro}\n\n"
"}  // namespace hilumi::msg\n\n#endif  // HILUMI_MSG_MESSAGE_TRAITS_H_\n")
file(COPY_FILE ${OUT}.tmp ${OUT} ONLY_IF_DIFFERENT)
file(REMOVE ${OUT}.tmp)
