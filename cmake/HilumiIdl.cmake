# Code generation from idl/ at build time. Nothing generated is committed.
#
# hilumi_generate_idl(IDL_DIR <dir> FILES <relative .idl paths>) defines:
#   hilumi_msg              C++ types (fastddsgen) + fastcdr serialisation, and
#                           hilumi/msg/message_traits.h (type names, type list)
#   hilumi_msg_fastdds_types  fastddsgen's Fast DDS TopicDataTypes (third-party style apps)
#   hilumi_msg_cyclone_c    idlc's C types and topic descriptors (third-party style apps)

find_program(HILUMI_FASTDDSGEN fastddsgen REQUIRED)
find_program(HILUMI_IDLC idlc REQUIRED)

function(hilumi_generate_idl)
  cmake_parse_arguments(ARG "" "IDL_DIR" "FILES" ${ARGN})
  set(gen_root ${CMAKE_BINARY_DIR}/generated)
  set(fast_dir ${gen_root}/fastdds)
  set(cyc_dir ${gen_root}/cyclone)
  set(traits_dir ${gen_root}/traits)

  set(idl_abs "")
  set(fast_types_src "")
  set(fast_pubsub_src "")
  set(cyc_src "")
  set(fast_outputs "")
  foreach(rel ${ARG_FILES})
    get_filename_component(sub ${rel} DIRECTORY)
    get_filename_component(stem ${rel} NAME_WE)
    set(abs ${ARG_IDL_DIR}/${rel})
    list(APPEND idl_abs ${abs})
    list(APPEND fast_types_src ${fast_dir}/${sub}/${stem}.cxx)
    list(APPEND fast_pubsub_src ${fast_dir}/${sub}/${stem}PubSubTypes.cxx)
    list(APPEND fast_outputs ${fast_dir}/${sub}/${stem}.cxx ${fast_dir}/${sub}/${stem}.h
         ${fast_dir}/${sub}/${stem}PubSubTypes.cxx ${fast_dir}/${sub}/${stem}PubSubTypes.h)
    # idlc: one invocation per file; it writes <stem>.c/.h into the output dir.
    add_custom_command(
      OUTPUT ${cyc_dir}/${sub}/${stem}.c ${cyc_dir}/${sub}/${stem}.h
      COMMAND ${CMAKE_COMMAND} -E make_directory ${cyc_dir}/${sub}
      COMMAND ${HILUMI_IDLC} -I ${ARG_IDL_DIR} -o ${cyc_dir}/${sub} ${abs}
      DEPENDS ${abs} ${idl_abs}
      COMMENT "idlc ${rel}"
      VERBATIM)
    list(APPEND cyc_src ${cyc_dir}/${sub}/${stem}.c)
  endforeach()

  # fastddsgen: one JVM start for all files (it is slow to start). Every file is
  # in the same sub-directory (idl/hilumi/), mirrored under the output dir.
  list(GET ARG_FILES 0 first)
  get_filename_component(sub ${first} DIRECTORY)
  add_custom_command(
    OUTPUT ${fast_outputs}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${fast_dir}/${sub}
    COMMAND ${HILUMI_FASTDDSGEN} -replace -cs -d ${fast_dir}/${sub} -I ${ARG_IDL_DIR} ${ARG_FILES}
    WORKING_DIRECTORY ${ARG_IDL_DIR}
    DEPENDS ${idl_abs}
    COMMENT "fastddsgen ${ARG_FILES}"
    VERBATIM)

  add_custom_command(
    OUTPUT ${traits_dir}/hilumi/msg/message_traits.h
    COMMAND ${CMAKE_COMMAND} -DOUT=${traits_dir}/hilumi/msg/message_traits.h
            "-DIDL_FILES=${idl_abs}" -P ${PROJECT_SOURCE_DIR}/cmake/GenerateMessageTraits.cmake
    DEPENDS ${idl_abs} ${PROJECT_SOURCE_DIR}/cmake/GenerateMessageTraits.cmake
    COMMENT "message traits from idl/"
    VERBATIM)

  add_library(hilumi_msg STATIC ${fast_types_src} ${traits_dir}/hilumi/msg/message_traits.h)
  target_include_directories(hilumi_msg PUBLIC ${fast_dir} ${traits_dir})
  target_link_libraries(hilumi_msg PUBLIC fastcdr)
  set_target_properties(hilumi_msg PROPERTIES POSITION_INDEPENDENT_CODE ON)

  add_library(hilumi_msg_fastdds_types STATIC ${fast_pubsub_src})
  target_link_libraries(hilumi_msg_fastdds_types PUBLIC hilumi_msg fastrtps)

  add_library(hilumi_msg_cyclone_c STATIC ${cyc_src})
  target_include_directories(hilumi_msg_cyclone_c PUBLIC ${cyc_dir})
  target_link_libraries(hilumi_msg_cyclone_c PUBLIC CycloneDDS::ddsc)
endfunction()
