"""Data: dataset schema and I/O, loader, transforms, normalisation statistics, importers."""
