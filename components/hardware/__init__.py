"""Hardware adapters (the devices the twin swaps in for simulated components) and emulators."""
