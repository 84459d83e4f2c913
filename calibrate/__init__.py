"""Gradient-based calibration of sediment rheology (losses, plain-JAX optimisers): see issue 4."""
__all__: list[str] = []
