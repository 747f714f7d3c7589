"""Hardware-in-the-loop adapter: the steer-by-wire rig over CAN as master units.

Where the rig boundary is:

* :mod:`hil.matrix` + ``sbw_rig.dbc``: the CAN matrix (cantools), AUTOSAR E2E
  profile 2 CRC and alive counters, bus load;
* :mod:`hil.safety`: pure checks and the latching safety state machine (written once in
  :mod:`fmus.sbw_common.safety`, which the ``*_rig`` systems' ``sbw_bus`` unit runs too);
* :mod:`hil.velocity`: velocity from encoder counts;
* :mod:`hil.realtime`: the loop clock (absolute deadlines, overruns);
* :mod:`hil.bus`: python-can buses from configuration, BLF/ASC traffic logs;
* :mod:`hil.rig`: rig configuration (TOML) and ``units_for`` (``cosim run --rig``);
* :mod:`hil.unit`: the session and the ``sbw_plant`` / ``driver`` units;
* :mod:`hil.emulator`: the virtual rig (plant model, driver, fault injection);
* :mod:`hil.hub`: a loopback socketcand-protocol hub for a rig in another process.
"""
