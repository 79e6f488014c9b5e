# UAV perception: tag detection and the bundle's pose (uav_agent/perception/config.py has every
# field with its unit and range; uav_agent/perception/README.md the measurements behind them).
calibration: calibration/sim_camera.yaml   # cv2.FileStorage calibration (configs/ or a path)
bundle: bundle.yaml                         # bundle layout (configs/ or a path)
detector:
  corner_refinement: subpix        # cornerSubPix: ~0.1 ms/frame; 'apriltag' costs far more
  corner_refinement_win_size_px: 5
  relative_corner_refinement_win_size: 0.3
  corner_refinement_max_iterations: 30
  corner_refinement_min_accuracy_px: 0.01
  adaptive_thresh_win_size_min_px: 3
  adaptive_thresh_win_size_max_px: 23
  adaptive_thresh_win_size_step_px: 10
  adaptive_thresh_constant: 7.0
  min_marker_perimeter_rate: 0.03  # 19 px perimeter at 640 px: below the 3 px/cell a tag needs anyway
  error_correction_rate: 0.6
  min_distance_to_border_px: 3
  edge_refinement: true            # corners from fitted edges: unbiased, unlike cornerSubPix on L-corners
  edge_samples_per_side: 16
  edge_profile_half_cells: 0.5
  edge_max_shift_cells: 0.6
  edge_min_cell_px: 1.6            # narrower cells across an edge (far, foreshortened): keep the detector's corners
  edge_max_line_rms_cells: 0.045  # ... or whose edge points scatter about a side's line by more (cells): not one clean edge
  nested_min_side_px: 16.0         # look inside a tag for its nested tag only when that would be this large
  nested_roi_side_px: 80.0         # ... in a region scaled so the nested tag spans 80 px (10 px per cell)
  min_marker_distance_rate: 0.05   # OpenCV's 0.125 merged the outer tag with its sheet's outline on the dark deck
                                   # near the image border (tests/perception/test_rendered_accuracy.py)
  track: true                      # search the previous frame's tags around where they were: on rendered
                                   # frames the full-frame candidate search over the ground is most of the cost
  track_margin_tags: 0.5           # tracked region: previous quiet zone + 0.5 tag sides + 24 px (motion at 30 Hz)
  track_margin_px: 24.0
  track_max_gap_s: 0.2             # only a frame that follows the last one (next seq, within 0.2 s) is tracked
  full_frame_every: 15             # and a full-frame search at least every 0.5 s (another tag, another level)
  first_pass_win_size_px: 7        # a full-frame search thresholds with one 7 px window first, every window
  first_pass_min_cell_px: 3.0      # only when that finds no tag with cells >= 3 px: cold 6.2 -> 2.5 ms (bench)
  first_pass_thresh_constant: 10.0 # ... at 10 grey levels (every window: 7), also in a tracked region: the ground's faint blobs
                                   # drop out, the print's border stays; cold 2.3 -> 1.6 ms (bench), same 141/143 poses
pose:
  min_corners: 4
  min_tag_side_px: 16.0            # tags smaller than this (2 px per cell) stay out of the PnP
  max_reprojection_error_px: 2.0
  range_min_m: 0.1
  range_max_m: 15.0
  corner_sigma_px: 0.1             # measured 0.02-0.08 px on synthetic views (noise 2-10, blur <= 0.8 px)
  unrefined_corner_sigma_px: 1.0  # a tag whose edges were not fitted (cells < 1.6 px): its cornerSubPix corners
  corner_sigma_from_residual: true
  min_dof_for_residual_sigma: 4
  lm_max_iterations: 20
