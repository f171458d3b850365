"""Wire-phantom measurements on validation ultrasound frames.

- :mod:`~planecal.wires.detect`: the wires' cross-sections as blobs (:func:`detect_blobs`);
- :mod:`~planecal.wires.register`: blobs assigned to the phantom's wires by registering their
  known point pattern (:func:`register_wires`);
- :mod:`~planecal.wires.driver`: both on every validation frame of a dataset.
"""

from planecal.wires.detect import Blobs, detect_blobs
from planecal.wires.register import WireRegistration, assign_wires, register_wires, wire_pattern

__all__ = ["Blobs", "WireRegistration", "assign_wires", "detect_blobs", "register_wires", "wire_pattern"]
