"""Payload identification from joint logs: log I/O, preprocessing, estimation, uncertainty, excitation.

One concept per module:

* :mod:`~adaptarm.identification.logs` -- the CSV log format, strict reading, writing, and a
  seeded degradation that makes a simulated log look like a real one;
* :mod:`~adaptarm.identification.preprocess` -- repeated rows, a uniform clock, zero-phase
  differentiation, identical filtering of torque and regressor, edge trimming;
* :mod:`~adaptarm.identification.regression` -- the residual torque and its payload regressor;
* :mod:`~adaptarm.identification.methods` -- weighted least squares, recursive least squares,
  RPEM, physically consistent full inertia;
* :mod:`~adaptarm.identification.uncertainty` -- HAC (Newey-West/Andrews) standard errors;
* :mod:`~adaptarm.identification.excitation` -- optimised finite Fourier series trajectories;
* :mod:`~adaptarm.identification.estimate` -- the ``adaptarm estimate`` pipeline and its outputs.
"""

__all__ = []
