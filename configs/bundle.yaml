# The AprilTag bundle on the UGV (common/bundle.py: schema, conventions, top view).
# N: the UGV frame (x forward, y left, z up); the bundle lies in N's plane z = 0, centred on N's
# origin. side_m: outer edge of a tag's black border (8 cells: 6 x 6 data + 1-cell border); each
# tag also needs a white quiet zone one cell wide. yaw_deg turns a tag about N's z.
#
# The paper's nested bundle: three concentric Tag36h11 tags, 5:1 side ratios (0.5 / 0.1 / 0.02 m).
# Why 5:1: a tag of side s/5 plus its one-cell (s/40) quiet zone is s/5 + 2 s/40 = s/4 wide,
# exactly the outer tag's central 2 x 2 data cells, so the nested tag replaces those cells and
# nothing else (the layout check allows a tag only there, or apart from the others).
#
# Why these sizes, for the simulated camera (fx = 241 px, fy = 228 px, 640 x 480):
# - outer 0.50 m, for range: at 5 m it spans 241 * 0.5 / 5 = 24 px, 3 px per cell, about the least
#   the detector decodes reliably (measured: detected from 0.5 m to 5 m and beyond, README);
#   it fills 241 x 228 px at 0.5 m, so it is still whole at 0.5 m when centred, and with its
#   quiet zone (0.625 m) it fits the deck of a UGV with a 0.5 m track (configs/vehicle.yaml).
# - middle 0.10 m, for close range: 24 px at 1 m, 48 px at 0.5 m, 120 px at 0.2 m, so the bundle
#   stays found when the outer tag is clipped by the image border (below ~0.5 m, or off-centre).
# - inner 0.02 m, for the last 0.1-0.3 m (landing): 48 px at 0.1 m.
#
# Why these ids (outer 27, middle 379, inner 492, all at yaw 0): a nested tag is read by the tag
# around it as its central 2 x 2 cells -- while the nested tag is too small to resolve, each of
# those cells averages one quadrant of it (quiet zone + border + a 3 x 3 block of data). The ids
# were searched (all 587 x 4 rotations) so that (a) each quadrant of the middle and of the inner
# tag is as far from half white as Tag36h11 allows (3 x 3 data blocks with <= 3 or >= 6 white
# cells: the read is black resp. white, never a coin toss), and (b) the outer tag's central bits
# equal what the middle reads as, and the middle's central bits what the inner reads as. On
# synthetic views at 3-4.5 m (outer) and 0.6-0.9 m (middle), up to 50 deg tilted, the outer tag
# shows 0.28 bit errors per frame on average and at most 2 (correctable: 36h11 corrects 3 at
# OpenCV's default error_correction_rate), the middle 0.64 / 2; random ids: 1.4-1.6 and up to 3,
# the best ids of a purely geometric model: 0.9 and up to 4 (tests/perception/test_bundle.py
# checks the bits, test_detector.py the detections). Once the nested tag is resolved and read,
# the detector's second pass restores the outer tag's own central cells
# (uav_agent/perception/detector.py).
family: tag36h11
tags:
  - id: 27
    side_m: 0.50
    center_in_N_m: [0.0, 0.0]
    yaw_deg: 0.0
  - id: 379
    side_m: 0.10
    center_in_N_m: [0.0, 0.0]
    yaw_deg: 0.0
  - id: 492
    side_m: 0.02
    center_in_N_m: [0.0, 0.0]
    yaw_deg: 0.0
