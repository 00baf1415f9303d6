"""Limits on what a damaged or hostile file can make ifdt do, where the command line moves them;
apart from the readers, so that the CLI names them without importing any."""

MIB = 1 << 20
#: the largest MCAP chunk read by default [bytes, uncompressed]: a chunk is decompressed whole,
#: and a damaged or hostile one may claim terabytes (writers make chunks of about 1-4 MiB)
MAX_CHUNK_BYTES = 256 * MIB
