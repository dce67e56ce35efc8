# libFuzzer targets (cmake --preset fuzz; see docs/testing.md for long runs). Each reads one
# kind of outside input with the code hilumi uses for it; a crash, hang, leak, ASan or
# UBSan report is a bug. Seed corpora and regression inputs live beside this file.
function(hilumi_add_fuzzer name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  hilumi_strict_warnings(${name})
endfunction()

hilumi_add_fuzzer(hilumi_fuzz_score_energy score_energy_fuzz.cc hilumi_cli_lib)
hilumi_add_fuzzer(hilumi_fuzz_manifest manifest_fuzz.cc hilumi_dataset)
hilumi_add_fuzzer(hilumi_fuzz_episode episode_fuzz.cc hilumi_dataset)
target_sources(hilumi_fuzz_episode PRIVATE sancov_counters.cc)
# child_reports.h tells hilumi's frames in a sanitizer report by their source path.
target_compile_definitions(hilumi_fuzz_episode PRIVATE HILUMI_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_source_files_properties(sancov_counters.cc PROPERTIES COMPILE_OPTIONS
                            -fno-sanitize=fuzzer-no-link)
