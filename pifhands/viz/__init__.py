"""All drawing: skeleton overlays (`draw`), metric plots (`plots`), training curves (`curves`),
threshold-grid heatmaps (`heatmaps`), the input-scale scan (`scale_scan`), the fields debugger
(`fields`) and the masking strategies' views (`masks`), on matplotlib's Agg canvas (`figure`) or OpenCV; nothing here
computes a metric.
"""
