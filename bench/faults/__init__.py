"""The fault matrix: one short lockstep scenario per fault, each judged (``clutch-bench faults``).

* :mod:`bench.faults.cases`: the matrix (:class:`~bench.faults.cases.FaultCase`), the built-in one
  and a TOML matrix file, and how a subset is chosen.
* :mod:`bench.faults.expect`: what the soft ECU must do for each case (code, detection deadline,
  reaction), from its diagnostics; for ``--real-ecu`` the codes from the mapping's ``[fault_codes]``.
* :mod:`bench.faults.judge`: the verdicts of one case from its recorded frames.
* :mod:`bench.faults.matrix`: running the cases on the sweep's executors.
* :mod:`bench.faults.outputs`: ``faults.md``, ``faults.csv`` and the JUnit XML.
"""
