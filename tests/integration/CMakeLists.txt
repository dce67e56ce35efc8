# Whole-command tests through build/hilumi, checked by independent Python code.
add_test(NAME integration.dataset_files_read_like_openpi_converter
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/dataset_interop.sh $<TARGET_FILE:hilumi>
                 ${CMAKE_CURRENT_BINARY_DIR}/dataset_interop)
set_tests_properties(integration.dataset_files_read_like_openpi_converter PROPERTIES
                     TIMEOUT 300 LABELS integration)
add_test(NAME integration.reference_models_meet_quality_figures
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/reference_quality.sh $<TARGET_FILE:hilumi>
                 ${CMAKE_CURRENT_BINARY_DIR}/reference_quality)
set_tests_properties(integration.reference_models_meet_quality_figures PROPERTIES
                     TIMEOUT 600 LABELS integration)
if(HILUMI_BUILD_TRANSPORT)
  # The README's main command with small settings: every process over DDS, checked by
  # independent readers of the files it left (h5py, sqlite3, hashlib).
  add_test(NAME integration.demo_runs_every_process_and_its_report_matches_the_files
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/demo.sh $<TARGET_FILE:hilumi>
                   ${CMAKE_CURRENT_BINARY_DIR}/demo)
  set_tests_properties(integration.demo_runs_every_process_and_its_report_matches_the_files
                       PROPERTIES TIMEOUT 600 LABELS integration)
endif()
