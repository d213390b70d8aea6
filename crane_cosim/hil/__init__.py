"""HIL bench: the co-simulation paced in real time, with a UDP signal bridge, a watchdog
and a reference controller (issue 13).

* :mod:`.pacer` -- the real-time clock plugged into :class:`~crane_cosim.engine.Execution`;
* :mod:`.bridge` -- the wire format (one place: pack/unpack, :func:`~.bridge.describe`),
  the UDP command source (a manipulator) and the state sender (an observer);
* :mod:`.watchdog` -- the safe stop (an input-filter manipulator);
* :mod:`.stats` -- fixed-size histograms (nothing grows per frame);
* :mod:`.bench` -- the wiring behind ``crane-cosim hil``;
* :mod:`.controller` -- the reference controller behind ``crane-cosim controller``.
"""
