"""Built-in pipeline stages; importing this package registers them."""
