# The transport layer: the only code that includes DDS headers.
add_library(hilumi_transport
  src/transport.cc src/qos.cc src/keys.cc src/executor.cc src/core.cc src/addressed_writers.cc
  src/inproc_backend.cc src/fastdds_backend.cc src/cyclonedds_backend.cc src/crc32c.cc
  src/segment_files.cc src/segment_sender.cc src/segment_receiver.cc)
target_include_directories(hilumi_transport PUBLIC include PRIVATE src)
target_link_libraries(hilumi_transport
  PUBLIC hilumi_base hilumi_msg Threads::Threads
  PRIVATE fastrtps CycloneDDS::ddsc OpenSSL::Crypto)
hilumi_strict_warnings(hilumi_transport)
# Vendor headers trip -Wshadow/-Wextra; they are not ours to fix.
set_source_files_properties(src/fastdds_backend.cc src/cyclonedds_backend.cc
  PROPERTIES COMPILE_OPTIONS "-Wno-shadow;-Wno-unused-parameter;-Wno-missing-field-initializers")

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_transport_test
    SOURCES test/cdr_test.cc test/keys_test.cc test/executor_test.cc test/inproc_test.cc test/behaviour_test.cc
            test/dds_backend_test.cc test/segment_transfer_test.cc
    LIBS hilumi_transport hilumi_msg_fastdds_types)
endif()
