"""Recorders of the checksum tests' data (``tests/data/*_checksums.json``)."""
