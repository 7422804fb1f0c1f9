"""The MCAP format on byte streams and buffers: records written fast, records read back with resync.

This layer knows MCAP and nothing of kamlog: no schema files, no JSON, no file policy (paths, locks,
when to flush). ``stream_writer`` writes a chunked, indexed MCAP file to any binary stream;
``scanner`` makes one verified pass over a file's bytes, resynchronising after damage; ``chunks``
decompresses, checks and splits one chunk; ``records`` holds the record framing they share. The
records themselves are mcap's (``mcap.records``, ``mcap.opcode``) wherever their speed allows.
"""
