"""The ``antmet`` command line: a thin layer over the library."""
