# Episode files (HDF5, ALOHA layout), dataset manifests with SHA-256, checks.
find_package(HDF5 REQUIRED COMPONENTS C HL)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(JPEG REQUIRED)

add_library(hilumi_dataset src/episode.cc src/image.cc src/hdf5_util.cc src/hdf5_episode.cc
                           src/episode_reader.cc src/manifest.cc)
target_include_directories(hilumi_dataset PUBLIC include)
target_include_directories(hilumi_dataset SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_link_libraries(hilumi_dataset
  PUBLIC hilumi_base opencv_core
  PRIVATE hilumi_math ${HDF5_C_LIBRARIES} ${HDF5_HL_LIBRARIES} ${HDF5_LIBRARIES} opencv_imgproc opencv_imgcodecs
          JPEG::JPEG
          nlohmann_json::nlohmann_json)
hilumi_strict_warnings(hilumi_dataset)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_dataset_test
    SOURCES test/hdf5_episode_test.cc test/manifest_test.cc test/image_test.cc
    LIBS hilumi_dataset opencv_core opencv_imgcodecs ${HDF5_C_LIBRARIES} ${HDF5_LIBRARIES})
  target_include_directories(hilumi_dataset_test SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS}
                             ${HDF5_INCLUDE_DIRS})
  target_compile_definitions(hilumi_dataset_test PRIVATE HILUMI_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
