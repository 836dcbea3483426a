"""All drawing: skeleton overlays (`draw`), metric plots (`plots`), training curves (`curves`),
threshold-grid heatmaps (`heatmaps`), the input-scale scan (`scale_scan`) and the fields debugger
(`fields`), on matplotlib's Agg canvas (`figure`) or OpenCV; nothing here computes a metric.
"""
