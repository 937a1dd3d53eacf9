"""Gap fillers, one module per method, and the registry that names them."""
