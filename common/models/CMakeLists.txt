# Built-in reference models (CPU, no downloads): observation features, the
# kNN stochastic policy, the MLP advantage model, and their model files.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
add_library(hilumi_models src/features.cc src/model_file.cc src/training_data.cc
                          src/advantage_model.cc src/reference_policy.cc src/episode_scoring.cc
                          src/feature_scaling.cc src/calibration.cc)
target_include_directories(hilumi_models PUBLIC include)
target_link_libraries(hilumi_models
  PUBLIC hilumi_base hilumi_dataset hilumi_math Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE opencv_core opencv_imgproc opencv_imgcodecs)
hilumi_strict_warnings(hilumi_models)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_models_test
    SOURCES test/features_test.cc test/model_file_test.cc test/models_test.cc
    LIBS hilumi_models hilumi_sim)
endif()
