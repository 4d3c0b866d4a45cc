"""Learning algorithms: networks, pure losses, buffers, and one algorithm a file."""
