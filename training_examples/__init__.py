"""Runnable examples that train or fit through torchflow (see README.md)."""
