add_subdirectory(core)
add_subdirectory(cluster)
add_subdirectory(cli)
add_subdirectory(ingest)
