"""Scene folders and outside formats: one module per format, the importers behind one interface."""
