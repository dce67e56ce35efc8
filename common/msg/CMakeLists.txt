# Types generated from idl/ for both vendors (see cmake/HilumiIdl.cmake).
hilumi_generate_idl(
  IDL_DIR ${PROJECT_SOURCE_DIR}/idl
  FILES hilumi/common.idl hilumi/inference.idl hilumi/status.idl hilumi/coordination.idl)
