"""Experiments of the paper, each a module with a reproduce() entry point."""
