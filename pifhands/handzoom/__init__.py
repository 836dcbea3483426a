"""The hand zoom stage: hands found by the scene network, cut out, enlarged and re-estimated.

A scene network sees a bench-world hand as two to five stride-8 cells; no amount of CPU
minutes makes those cells place finger joints to a pixel. The zoom stage takes each hand the
scene network found (its box from its joints, else from the forearm), resamples it so that the
hand spans a fixed size, and estimates its 21 joints with a small top-down network that starts
from the mean hand pose in the box and learns corrections (`network.HandZoomNet`). The joints are
mapped back to the image and replace the scene network's hand joints where they score higher.

Modules: `groups` (which keypoints of a model form a hand, as data), `crops` (crop geometry and
resampling), `network` (the zoom network), `bank` (training crops cut once from records),
`train` (the time-budgeted trainer), `stage` (refining predicted instances; its checkpoint).
"""
