"""Helpers several test modules share (fakes, scenes, runners); imported as ``tests.support``."""
