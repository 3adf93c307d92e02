"""Beams: cross-sections, the 3D beam element (linear and corotational, Timoshenko or
Euler-Bernoulli), a general frame of beams and its static solve. Imports `mechanism.core`.
"""
