"""Build the generated C into Python extensions with cffi, and wrap the guidance steps as law objects."""
