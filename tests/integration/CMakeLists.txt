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
