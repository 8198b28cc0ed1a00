"""Files: the zarr shard writer and reader, the manifest and info file."""
