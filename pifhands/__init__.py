"""pifhands: bottom-up multi-person 2D hand and body pose estimation with composite fields."""
__version__ = "0.1.0"


def __getattr__(name: str):
    """`pifhands.Predictor`, imported on first use (keeps `import pifhands` light)."""
    if name == "Predictor":
        from pifhands.inference.predictor import Predictor

        return Predictor
    raise AttributeError(f"module 'pifhands' has no attribute {name!r}")
