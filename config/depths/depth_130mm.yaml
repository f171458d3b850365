# The default probe at 130 mm depth with the display fitted to the depth as a scanner zooms
# (scanner.fit_depth), the same marker mount: one of a depth series (docs/imaging_model.md).
probe: {depth_mm: 130.0}
scanner: {fit_depth: true}
