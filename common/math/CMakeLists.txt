# The HIL-UMI math: chunk distance, Energy Score, progress targets, cutoffs,
# Mix, ACBC labels. No DDS dependency.
add_library(hilumi_math src/action.cc src/energy_score.cc src/progress.cc src/advantage.cc
                        src/mix.cc)
target_include_directories(hilumi_math PUBLIC include)
target_link_libraries(hilumi_math PUBLIC hilumi_base Eigen3::Eigen)
hilumi_strict_warnings(hilumi_math)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_math_test
    SOURCES test/action_test.cc test/energy_score_test.cc test/progress_test.cc
            test/advantage_test.cc test/mix_test.cc
    LIBS hilumi_math)
endif()
