# The default probe at 60 mm depth: the display zoomed to the depth (scanner.fit_depth: 0.148 mm
# per px), the same marker mount; the probe held near the floor (docs/imaging_model.md).
probe: {depth_mm: 60.0}
scanner: {fit_depth: true}
motion: {height_mm: [18.0, 45.0], region_mm: [70.0, 40.0]}
distractors: {reverberation_height_mm: [18.0, 24.0]}
