%YAML 1.2
---
# The simulated camera (configs/vehicle.yaml camera: MVSUA, 640x480, 106 x 93 deg): the default
# calibration of the UAV agent's detector and of the simulator's renderer, in the format OpenCV's
# calibration tools write (cv2.FileStorage; common.camera.load_calibration reads it).
# camera_matrix: from the fields of view (common.camera.CameraCalibration.from_camera_config):
# fx = 320 / tan(53 deg) = 241.14 px, fy = 240 / tan(46.5 deg) = 227.74 px, principal point at the
# image centre ((W - 1)/2, (H - 1)/2) = (319.5, 239.5) in OpenCV pixel coordinates, no skew.
# distortion_coefficients (k1, k2, p1, p2, k3): chosen by hand, not measured on a real lens: a mild
# barrel distortion of the order a calibrated wide-angle M12 lens shows after good lens
# selection (real 100-120 deg lenses often calibrate to k1 ~ -0.3), with a small decentring
# (tangential) part. It moves the image corners ~39 px, the left/right edge midpoints ~28 px and
# the top/bottom ones ~16 px inward; r_d(r_u) stays monotonic for all r_u, and barrel distortion keeps the whole pinhole
# field of view (what the MPC's visibility model assumes) inside the distorted image.
# Regenerate: CameraCalibration.from_camera_config(CameraConfig(), dist=[...]) + save_calibration.
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 241.13729603289417, 0., 319.5, 0., 227.75149601157113, 239.5,
       0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.059999999999999998, 0.01, 0.00040000000000000002,
       -0.00029999999999999997, 0. ]
