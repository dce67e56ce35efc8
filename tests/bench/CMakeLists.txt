find_package(benchmark REQUIRED)
add_executable(hilumi_math_bench math_bench.cc)
target_link_libraries(hilumi_math_bench PRIVATE hilumi_math benchmark::benchmark)
hilumi_strict_warnings(hilumi_math_bench)

add_executable(hilumi_sim_bench sim_bench.cc)
target_link_libraries(hilumi_sim_bench PRIVATE hilumi_sim hilumi_models benchmark::benchmark)
hilumi_strict_warnings(hilumi_sim_bench)

# Transport benchmarks (docs/performance.md): hilumi's request/reply and
# pub/sub against raw DDS programs built from idl/ alone. Separate processes,
# so not Google Benchmark and not in ctest: tests/bench/run_transport_bench.sh
# runs them.
add_executable(hilumi_transport_bench transport/transport_bench.cc)
target_link_libraries(hilumi_transport_bench PRIVATE hilumi_transport CLI11::CLI11)
hilumi_strict_warnings(hilumi_transport_bench)

# The raw baselines: only idl/-generated code and the vendor's API.
add_executable(hilumi_raw_fastdds_bench transport/raw_fastdds_bench.cc)
target_link_libraries(hilumi_raw_fastdds_bench PRIVATE hilumi_msg_fastdds_types fastrtps
                      CLI11::CLI11 Threads::Threads)
hilumi_strict_warnings(hilumi_raw_fastdds_bench)
add_executable(hilumi_raw_cyclone_bench transport/raw_cyclone_bench.cc)
target_link_libraries(hilumi_raw_cyclone_bench PRIVATE hilumi_msg_cyclone_c CLI11::CLI11
                      Threads::Threads)
hilumi_strict_warnings(hilumi_raw_cyclone_bench)
# The inference pool benchmark's client (tests/bench/run_pool_bench.sh).
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
add_executable(hilumi_pool_bench pool_bench.cc)
target_include_directories(hilumi_pool_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hilumi_pool_bench PRIVATE hilumi_inference CLI11::CLI11 opencv_core
                      opencv_imgproc opencv_imgcodecs)
hilumi_strict_warnings(hilumi_pool_bench)

# Vendor headers trip -Wshadow/-Wextra; they are not ours to fix.
set_source_files_properties(transport/raw_fastdds_bench.cc transport/raw_cyclone_bench.cc
  PROPERTIES COMPILE_OPTIONS "-Wno-shadow;-Wno-unused-parameter;-Wno-missing-field-initializers")

# A smoke test of the three programs, not a performance test (label
# bench-smoke): a few round trips per vendor pair and a short stream, checking
# that replies arrive and the CSV lines parse. Domains 161..167 (free in the
# ctest suite's map, docs/testing.md; run_transport_bench.sh keeps to 220..232).
if(HILUMI_BUILD_TESTS)
  add_test(NAME bench.transport_programs_smoke
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/transport_smoke.sh ${CMAKE_CURRENT_BINARY_DIR} 161)
  set_tests_properties(bench.transport_programs_smoke PROPERTIES TIMEOUT 120 LABELS bench-smoke)
endif()

# The coordinator ledger's lease grants per second (Google Benchmark).
add_executable(hilumi_coordinator_bench coordinator_bench.cc)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SQLITE3 REQUIRED IMPORTED_TARGET sqlite3)
target_link_libraries(hilumi_coordinator_bench PRIVATE hilumi_coordinator benchmark::benchmark
                      PkgConfig::SQLITE3)
hilumi_strict_warnings(hilumi_coordinator_bench)

# The station side of the coordinator's segment ingest benchmark (run_ingest_bench.sh).
if(HILUMI_BUILD_TRANSPORT)
  add_executable(hilumi_ingest_bench ingest_bench.cc)
  target_link_libraries(hilumi_ingest_bench PRIVATE hilumi_transport hilumi_dataset CLI11::CLI11
                        opencv_core opencv_imgcodecs)
  hilumi_strict_warnings(hilumi_ingest_bench)
  if(HILUMI_BUILD_TESTS)
    # The script end to end on 2 small files (label bench-smoke, not a performance test).
    add_test(NAME bench.ingest_script_smoke
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_ingest_bench.sh ${CMAKE_BINARY_DIR} 2 30 1 219)
    set_tests_properties(bench.ingest_script_smoke PROPERTIES TIMEOUT 120 LABELS bench-smoke)
  endif()
endif()

# Per-frame CPU cost of a station, rendering excluded (docs/performance.md).
if(HILUMI_BUILD_TRANSPORT)
  add_executable(hilumi_station_bench station_bench.cc)
  target_link_libraries(hilumi_station_bench PRIVATE hilumi_stations benchmark::benchmark)
  hilumi_strict_warnings(hilumi_station_bench)
endif()
