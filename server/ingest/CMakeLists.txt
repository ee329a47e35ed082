# rendasunder-ingest in bin/: a shell wrapper that runs the Python ingester (python -m ingest)
# with server/ on PYTHONPATH, from the venv that scripts/setup.sh makes.
set(RENDASUNDER_PYTHON "${PROJECT_SOURCE_DIR}/.venv/bin/python" CACHE FILEPATH
    "The Python that runs rendasunder-ingest (python3 on PATH if it is missing)")
configure_file(rendasunder-ingest.in ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/rendasunder-ingest @ONLY
               FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE
                                WORLD_READ WORLD_EXECUTE)
