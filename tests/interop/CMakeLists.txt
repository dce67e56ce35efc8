# Multi-process interop tests: Fast DDS <-> Cyclone DDS, and third-party
# applications built from idl/ alone.
add_executable(hilumi_interop_peer interop_peer.cc)
target_link_libraries(hilumi_interop_peer PRIVATE hilumi_transport CLI11::CLI11)
hilumi_strict_warnings(hilumi_interop_peer)

add_test(NAME interop.fastdds_cyclonedds_every_topic
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_pair.sh $<TARGET_FILE:hilumi_interop_peer> 150
         WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(interop.fastdds_cyclonedds_every_topic PROPERTIES TIMEOUT 120 LABELS interop)

# Third-party C application from idl/ alone (idlc types + Cyclone C API).
add_executable(third_party_cyclone_reader third_party_cyclone_reader.c)
target_link_libraries(third_party_cyclone_reader PRIVATE hilumi_msg_cyclone_c)
add_test(NAME interop.third_party_c_reader_reads_fastdds_publisher
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_third_party.sh
                 $<TARGET_FILE:hilumi_interop_peer> $<TARGET_FILE:third_party_cyclone_reader> 160
         WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(interop.third_party_c_reader_reads_fastdds_publisher PROPERTIES
                     TIMEOUT 120 LABELS interop)

# The factory behind the cross-vendor test sets every field of every IDL struct.
add_test(NAME interop.sample_factory_sets_every_idl_field
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_factory_covers_idl.py
                 ${PROJECT_SOURCE_DIR}/idl ${CMAKE_CURRENT_SOURCE_DIR}/sample_factory.h)
set_tests_properties(interop.sample_factory_sets_every_idl_field PROPERTIES LABELS interop)

# Segment transfer between processes of both vendors, each side killed with
# SIGKILL mid-transfer and restarted (domains 140, 141).
add_executable(hilumi_segment_peer segment_peer.cc)
target_link_libraries(hilumi_segment_peer PRIVATE hilumi_transport CLI11::CLI11)
hilumi_strict_warnings(hilumi_segment_peer)
add_test(NAME interop.segment_transfer_survives_kill_9_of_either_side
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_segment_kill.sh
                 $<TARGET_FILE:hilumi_segment_peer> 140
         WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(interop.segment_transfer_survives_kill_9_of_either_side PROPERTIES
                     TIMEOUT 300 LABELS interop)

# The inference server pool across processes and vendors: a server killed with
# SIGKILL mid-run (domains 120-123), a model version hot-swapped mid-run
# (domains 124-127). Each runs 4 vendor combinations of 6 s.
add_executable(hilumi_pool_driver pool_driver.cc)
target_link_libraries(hilumi_pool_driver PRIVATE hilumi_inference CLI11::CLI11)
hilumi_strict_warnings(hilumi_pool_driver)
add_test(NAME interop.pool_survives_a_server_killed_mid_run
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_pool.sh $<TARGET_FILE:hilumi>
                 $<TARGET_FILE:hilumi_pool_driver> failover 120)
add_test(NAME interop.pool_hot_swaps_a_model_version_without_a_failed_request
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_pool.sh $<TARGET_FILE:hilumi>
                 $<TARGET_FILE:hilumi_pool_driver> hotswap 124)
set_tests_properties(interop.pool_survives_a_server_killed_mid_run
                     interop.pool_hot_swaps_a_model_version_without_a_failed_request
                     PROPERTIES TIMEOUT 240 LABELS interop RUN_SERIAL TRUE)
