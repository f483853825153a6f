"""Talking to a Khepera: protocol grammar and the serial driver."""
