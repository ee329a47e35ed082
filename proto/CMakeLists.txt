# The wire protocol, generated into the build tree (nothing generated is committed).
# C++ includes it as "rendasunder/v1/render.pb.h".
set(RENDASUNDER_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen)
# CMake 3.25's protobuf_generate does not create its output directory.
file(MAKE_DIRECTORY ${RENDASUNDER_PROTO_OUT}/rendasunder/v1)

add_library(rendasunder_proto rendasunder/v1/render.proto)
# Without APPEND_PATH, protoc gets -I ${CMAKE_CURRENT_SOURCE_DIR} and the outputs keep the
# package path (gen/rendasunder/v1/render.pb.*), where CMake expects them.
protobuf_generate(TARGET rendasunder_proto LANGUAGE cpp PROTOC_OUT_DIR ${RENDASUNDER_PROTO_OUT})
# SYSTEM: no warnings from generated code in the targets that include it; none here either.
target_include_directories(rendasunder_proto SYSTEM PUBLIC ${RENDASUNDER_PROTO_OUT})
target_compile_options(rendasunder_proto PRIVATE -w)
target_link_libraries(rendasunder_proto PUBLIC protobuf::libprotobuf)
