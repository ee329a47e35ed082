# The wire protocol, generated into the build tree (nothing generated is committed).
# C++ includes it as "rendasunder/v1/render.pb.h"; Python imports rendasunder.v1.render_pb2 from
# ${CMAKE_BINARY_DIR}/python (the gateway and the tests put that on sys.path).
set(RENDASUNDER_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(RENDASUNDER_PYTHON_OUT ${CMAKE_BINARY_DIR}/python)
# CMake 3.25's protobuf_generate does not create its output directory.
file(MAKE_DIRECTORY ${RENDASUNDER_PROTO_OUT}/rendasunder/v1 ${RENDASUNDER_PYTHON_OUT})

set(RENDASUNDER_PROTOS rendasunder/v1/render.proto rendasunder/v1/session.proto)
add_library(rendasunder_proto ${RENDASUNDER_PROTOS})
# Without APPEND_PATH, protoc gets -I ${CMAKE_CURRENT_SOURCE_DIR} and the outputs keep the
# package path (gen/rendasunder/v1/render.pb.*), where CMake expects them.
protobuf_generate(TARGET rendasunder_proto LANGUAGE cpp PROTOC_OUT_DIR ${RENDASUNDER_PROTO_OUT})
# SYSTEM: no warnings from generated code in the targets that include it; none here either.
target_include_directories(rendasunder_proto SYSTEM PUBLIC ${RENDASUNDER_PROTO_OUT})
target_compile_options(rendasunder_proto PRIVATE -w)
target_link_libraries(rendasunder_proto PUBLIC protobuf::libprotobuf)

# Python, for the gateway and the tests.
set(python_outputs)
foreach(proto ${RENDASUNDER_PROTOS})
  string(REGEX REPLACE "\\.proto$" "_pb2.py" py ${proto})
  list(APPEND python_outputs ${RENDASUNDER_PYTHON_OUT}/${py})
endforeach()
add_custom_command(
  OUTPUT ${python_outputs}
  COMMAND protobuf::protoc -I ${CMAKE_CURRENT_SOURCE_DIR} --python_out=${RENDASUNDER_PYTHON_OUT}
          ${RENDASUNDER_PROTOS}
  DEPENDS ${RENDASUNDER_PROTOS}
  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
  COMMENT "protoc: Python for the gateway")
add_custom_target(rendasunder_proto_python ALL DEPENDS ${python_outputs})
