"""The repeatability study of the paper (section 6).

- :mod:`~planecal.study.trials`: trials of N frames drawn at random, each calibrated;
- :mod:`~planecal.study.evaluate`: PRA / reprojection of every trial on the wire phantom, and
  errors against the all-frame calibration and ground truth;
- :mod:`~planecal.study.tables`: Table 1 (CSV, Markdown);
- :mod:`~planecal.study.figures`: Figs. 9, 11, 12.
"""
