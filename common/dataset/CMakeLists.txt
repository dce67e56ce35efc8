# Episode files (HDF5, ALOHA layout), dataset manifests with SHA-256, checks.
find_package(HDF5 REQUIRED COMPONENTS C HL)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(JPEG REQUIRED)

# hilumi_dataset is what the rest links. Its HDF5 reading half, hilumi_dataset_hdf5, is also
# the program hilumi-episode-reader, in which every file is parsed (next to build/hilumi; the
# library finds this build's copy by its path); it leaves out the image code so the program
# starts without loading OpenCV and its codecs.
add_library(hilumi_dataset_hdf5 src/episode.cc src/episode_load.cc src/episode_reader.cc
                                src/hdf5_util.cc)
add_library(hilumi_dataset_core src/image.cc src/hdf5_episode.cc src/manifest.cc)
foreach(lib hilumi_dataset_hdf5 hilumi_dataset_core)
  target_include_directories(${lib} PUBLIC include)
  target_include_directories(${lib} SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
  hilumi_strict_warnings(${lib})
endforeach()
target_link_libraries(hilumi_dataset_hdf5
  PUBLIC hilumi_base
  PRIVATE hilumi_math ${HDF5_C_LIBRARIES} ${HDF5_HL_LIBRARIES} ${HDF5_LIBRARIES})
# image.h's limits (kMaxImageBytes, kMaxImageSide) only: it links no OpenCV.
target_include_directories(hilumi_dataset_hdf5 SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(hilumi_dataset_hdf5
  PRIVATE HILUMI_EPISODE_READER_BUILD_PATH="$<TARGET_FILE:hilumi-episode-reader>")
target_link_libraries(hilumi_dataset_core
  PUBLIC hilumi_base opencv_core
  PRIVATE hilumi_dataset_hdf5 hilumi_math ${HDF5_C_LIBRARIES} ${HDF5_HL_LIBRARIES} ${HDF5_LIBRARIES}
          opencv_imgproc opencv_imgcodecs JPEG::JPEG nlohmann_json::nlohmann_json)

add_executable(hilumi-episode-reader src/episode_reader_main.cc)
target_link_libraries(hilumi-episode-reader PRIVATE hilumi_dataset_hdf5)
target_link_options(hilumi-episode-reader PRIVATE -Wl,--as-needed)
set_target_properties(hilumi-episode-reader PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
hilumi_strict_warnings(hilumi-episode-reader)

add_library(hilumi_dataset INTERFACE)
target_link_libraries(hilumi_dataset INTERFACE hilumi_dataset_core)
add_dependencies(hilumi_dataset hilumi-episode-reader)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_dataset_test
    SOURCES test/hdf5_episode_test.cc test/manifest_test.cc test/image_test.cc
    LIBS hilumi_dataset opencv_core opencv_imgcodecs ${HDF5_C_LIBRARIES} ${HDF5_LIBRARIES})
  target_include_directories(hilumi_dataset_test SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS}
                             ${HDF5_INCLUDE_DIRS})
  target_compile_definitions(hilumi_dataset_test PRIVATE HILUMI_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    HILUMI_EPISODE_READER_BUILD_PATH="$<TARGET_FILE:hilumi-episode-reader>")
endif()
