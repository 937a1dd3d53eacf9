"""Reading and writing files: C3D (with its pre-check), TRC, Parquet, model directories."""
