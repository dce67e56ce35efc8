# The simulated tabletop task: world, renderer, scripted operator, demos and
# closed-loop evaluation. No DDS dependency.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
add_library(hilumi_sim src/world.cc src/renderer.cc src/scripted_operator.cc src/episodes.cc)
target_include_directories(hilumi_sim PUBLIC include)
target_link_libraries(hilumi_sim PUBLIC hilumi_base hilumi_dataset hilumi_math Eigen3::Eigen opencv_core
                      PRIVATE opencv_imgproc opencv_imgcodecs)
hilumi_strict_warnings(hilumi_sim)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_sim_test SOURCES test/world_test.cc test/episodes_test.cc
                   LIBS hilumi_sim opencv_imgcodecs)
endif()
