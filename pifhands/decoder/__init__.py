"""The greedy composite-field decoder."""
from pifhands.decoder.greedy import CompositeFieldDecoder, DecoderConfig, Grown, decode

__all__ = ["CompositeFieldDecoder", "DecoderConfig", "Grown", "decode"]
