"""Composite fields: the field contract (`meta`), the CIF/CAF target encoders (`encoder`), the
horizontal flip of targets and fields (`flip`) and the oracle's fields from ground truth (`oracle`).

    >>> from pifhands.fields.meta import field_shape
    >>> field_shape(641, 481, 8)
    (61, 81)
"""
