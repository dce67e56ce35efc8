# Multi-process interop tests: Fast DDS <-> Cyclone DDS, and third-party
# applications built from idl/ alone.
add_executable(hilumi_interop_peer interop_peer.cc)
target_link_libraries(hilumi_interop_peer PRIVATE hilumi_transport CLI11::CLI11)
hilumi_strict_warnings(hilumi_interop_peer)

add_test(NAME interop.fastdds_cyclonedds_every_topic
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_pair.sh $<TARGET_FILE:hilumi_interop_peer> 150
         WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(interop.fastdds_cyclonedds_every_topic PROPERTIES TIMEOUT 120 LABELS interop)
