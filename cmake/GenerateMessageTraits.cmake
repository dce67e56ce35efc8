# Writes hilumi/msg/message_traits.h from the IDL files: the DDS type name of
# every struct, how many leading @key string fields it has, and an X-macro
# over all of them. Run with cmake -P.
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
  # Struct bodies hold fields only (no nested braces). ';' would split CMake
  # lists, so fields are separated by '|' while parsing.
  string(REPLACE ";" "|" text "${text}")
  string(REGEX MATCHALL "struct[ \t\n]+[A-Za-z_][A-Za-z0-9_]*[ \t\n]*{[^}]*}" decls "${text}")
  foreach(decl ${decls})
    string(REGEX REPLACE "struct[ \t\n]+([A-Za-z_][A-Za-z0-9_]*).*" "\\1" name "${decl}")
    string(REGEX REPLACE "^[^{]*{([^}]*)}$" "\\1" fields "${decl}")
    # Keys: hilumi keys are the leading fields, all of type string (the
    # transport computes key hashes from them: common/transport/src/keys.cc).
    string(REPLACE "|" ";" field_list "${fields}")
    set(keys 0)
    set(in_keys TRUE)
    foreach(field ${field_list})
      if(field MATCHES "@key")
        if(NOT in_keys OR NOT field MATCHES "^[ \t\n]*@key[ \t\n]+string[ \t\n]+[A-Za-z_]")
          message(FATAL_ERROR "${idl}: ${name}: @key fields must be the leading fields and strings")
        endif()
        math(EXPR keys "${keys} + 1")
      elseif(field MATCHES "[A-Za-z]")
        set(in_keys FALSE)
      endif()
    endforeach()
    string(APPEND body "template <>\nstruct MessageTraits<${name}> {\n"
                       "  static constexpr const char* kTypeName = \"hilumi::msg::${name}\";\n"
                       "  static constexpr const char* kShortName = \"${name}\";\n"
                       "  static constexpr int kKeyStrings = ${keys};  // leading @key string fields\n"
                       "};\n\n")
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
