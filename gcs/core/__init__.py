"""The core: the pure math of the method.

Models, sets, prediction, safety, MPC, own-state compensation and the mission step;
no I/O, and imports only the base (:mod:`gcs`).
"""
