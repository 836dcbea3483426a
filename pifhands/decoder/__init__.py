"""The greedy composite-field decoder."""
from .greedy import CompositeFieldDecoder, DecoderConfig, Grown, decode

__all__ = ["CompositeFieldDecoder", "DecoderConfig", "Grown", "decode"]
