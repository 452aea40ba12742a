"""Loop bodies (written once, scalar, allocation-free) and the CPU launchers around them."""
