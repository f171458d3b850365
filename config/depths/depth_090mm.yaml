# The default probe at 90 mm depth: the display zoomed to the depth (scanner.fit_depth: 0.213 mm
# per px instead of 0.300), the same marker mount; the probe held nearer to the floor so that the
# floor stays in the fan (docs/imaging_model.md).
probe: {depth_mm: 90.0}
scanner: {fit_depth: true}
motion: {height_mm: [25.0, 70.0]}
