"""A Khepera without hardware: world physics, device emulator, synthetic overhead camera."""
