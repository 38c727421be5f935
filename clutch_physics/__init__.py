"""What the plant emulator and the soft ECU legitimately share, and neither node owns.

* :mod:`clutch_physics.nominal`: the nominal data sheets of docs/model.md 3.1-3.4 (Table 1 and the
  estimated values, the orifice-area and spring tables) and the pipeline presets of 3.6.
* :mod:`clutch_physics.orifice`: the orifice law as physics (eq. 3), including the closed form of
  an orifice in series with a resistance (docs/model.md 2.6).
* :mod:`clutch_physics.tables`: clamped piecewise-linear tables, as compiled and plain functions.

A production ECU team has the same data sheets and the same physics, never the emulator's
objects: this package imports neither ``plant_emulator`` nor ``soft_ecu``.
"""
