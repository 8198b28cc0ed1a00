"""The test suite (a package, so that ``tests.tools`` never clashes with ``tools``)."""
