"""A software RASID drive (emulator) that stands in for the hardware."""
