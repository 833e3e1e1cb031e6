"""Hardware adapters of a module (twin, later OPC UA) and the safety layer around them."""
