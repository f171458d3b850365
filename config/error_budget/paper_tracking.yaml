# The paper's tracking, as simulation overrides (the error budget's paper_tracking source).
# The paper (section 6) states the camera only: a PointGrey Grasshopper2 watching a
# checkerboard on the transducer and one on the phantom. planecal's default camera is
# already a Grasshopper2 (GS2-FW-14S5, 1384 x 1032, 6.45 um). Lens, distance and board sizes
# are NOT stated; the values below are assumptions of a set-up that sees the whole tank:
camera:
  focal_mm: 8.0                          # a wider C-mount lens (default 12 mm)
  position_mm: [64.0, -774.0, 1084.0]    # 1.6 x farther along the same line of sight (~1.36 m)
boards:
  probe: {rows: 4, columns: 5, square_mm: 8.0}   # a smaller board on the transducer (default 5 x 6, 10 mm)
