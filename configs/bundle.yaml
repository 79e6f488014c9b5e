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
#   the detector decodes and locates well (measured, uav_agent/perception/README.md: found from
#   0.5 m to 5 m at view tilts up to 60 deg, position error <= 0.6 cm up to 45 deg);
#   it fills 241 x 228 px at 0.5 m, so it is still whole at 0.5 m when centred, and with its
#   quiet zone (0.625 m) it fits the deck of a UGV with a 0.5 m track (configs/vehicle.yaml).
# - middle 0.10 m, for close range: 24 px at 1 m, 48 px at 0.5 m, 120 px at 0.2 m, so the bundle
#   stays found when the outer tag is clipped by the image border (below ~0.5 m, or off-centre).
# - inner 0.02 m, for the last 0.1-0.3 m (landing): 48 px at 0.1 m.
#
# Why these ids (outer 27, middle 379, inner 492, all at yaw 0): a nested tag is read by the tag
# around it as that tag's central 2 x 2 cells -- while the nested tag is too small to resolve, each
# of those cells averages one quadrant of it (quiet zone + border + a 3 x 3 block of data). The ids
# were searched (all 587 ids x 4 rotations) so that (a) every quadrant of the middle and of the
# inner tag is as far from half white as Tag36h11 allows (3 x 3 blocks with <= 3 or >= 6 white
# cells: read as black resp. white, never a coin toss), and (b) the outer tag's central bits equal
# what the middle tag reads as, and the middle's central bits what the inner reads as. Measured
# with the real detector on synthetic views at 3-5 m (the middle tag a few pixels wide): the outer
# tag reads with 0 corrected bits in 14 of 18 views, with <= 1 in 17, <= 2 in all 18 (36h11
# corrects 3 at OpenCV's default error_correction_rate); an outer id with the opposite central bits
# reads with <= 2 in only 2 of 18 (tests/perception/test_bundle.py checks both).
# OpenCV 5.1 never identifies a tag that contains an identified tag; the detector therefore looks
# for each nesting level with a dictionary of that level's ids only (uav_agent/perception/detector.py).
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
