"""navidiff: socially-aware robot navigation in crowds on TorchRL."""
__version__ = "0.1.0"
