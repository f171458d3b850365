format_version: 1
name: plus-single-wall
description: >
  Real tracked freehand sweep over the flat floor of a water tank (PLUS toolkit test data,
  SingleWallCalibrationTest.mha; see README.md). The floor's pose in the tracker's Reference
  frame is unknown: it is estimated with the calibration (11 unknowns).
tracking: tracker
ultrasound:
  image_size: [488, 356]
  # MmPerPixelInX/Y of PlusConfiguration_File_SingleWallCalibrationAlgoTest.xml (50 mm / 488 px,
  # 40 mm / 356 px): the spacing PLUS's test assumed, used here for plausibility only.
  nominal_spacing_mm: [0.1024590163934426, 0.1123595505617978]
  depth_mm: 40
speed_of_sound_m_s:
  scanner: 1540
  calibration_medium: 1482
phantoms:
  tank_floor:
    pose: unknown
sequences:
  floor_sweep:
    phantom: tank_floor
    plus: {file: SingleWallCalibrationTest.mha, transform: ProbeToReference, frames: all}
