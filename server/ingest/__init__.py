"""rendasunder-ingest: converts a raw, NRRD, NIfTI or DICOM volume into the brick store of
FORMAT.md (chunked levels, ranges, histogram, meta.json), streaming it Z-slab by Z-slab.

    sources.py   the readers: one Volume (dims, spacing, orientation, slabs) per input
    paths.py     where an input may lead: NRRD data files beside their header, an input root
    rescale.py   to 8 or 16 bits: DICOM window, robust percentiles, a given window, or as is
    store.py     the writer: chunks, ranges, coarse levels, histogram, sha256, meta.json
    cli.py       options, the partial folder and its atomic rename, errors, signals, progress
"""
