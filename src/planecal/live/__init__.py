"""Live, guided calibration over OpenIGTLink: ``planecal live`` and ``planecal serve``.

- :mod:`~planecal.live.igtl`: the OpenIGTLink transport (messages packed and parsed by ``pyigtl``);
- :mod:`~planecal.live.pairing`: images paired with tracker poses by time stamp;
- :mod:`~planecal.live.selection`: near-duplicate frames dropped;
- :mod:`~planecal.live.modes`: plane unknown, or the known plane of a dataset;
- :mod:`~planecal.live.recalibrate`: one recalibration (library result or provisional estimate);
- :mod:`~planecal.live.session`: the session's state, background recalibration, guidance, stop rule;
- :mod:`~planecal.live.display`: the terminal line and the Rerun viewer;
- :mod:`~planecal.live.outputs`: the calibration files, the recording and its dataset folder;
- :mod:`~planecal.live.client`: ``planecal live``; :mod:`~planecal.live.serve`: ``planecal serve``;
- :mod:`~planecal.live.operator_study`, :mod:`~planecal.live.bench`: the simulated operators, the
  latency benchmark. See docs/live.md.
"""
