"""Simulated acquisition sessions in the drop-in dataset format.

A stationary camera tracks a checkerboard on a curvilinear probe in a water tank; the probe
scans a floor plane, a multi-plane phantom and a 403 GS LE-like wire phantom. Camera images
are ray-traced through the lens model; ultrasound frames are formed from scatterers, the
elevation beam, depth-dependent PSFs, attenuation/TGC, noise and the scanner's speed-of-sound
mapping. See docs/simulation.md.

>>> from planecal.simulate import simulate_session
>>> simulate_session("data/sim_small", seed=1,
...                  config={"session": {"n_single_plane": 4}})   # doctest: +SKIP
"""

from planecal.simulate.config import default_config, load_config
from planecal.simulate.session import Session, main_simulate, simulate_session
from planecal.simulate.streams import simulate_streams

__all__ = ["Session", "default_config", "load_config", "main_simulate", "simulate_session", "simulate_streams"]
