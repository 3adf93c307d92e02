"""The solver core: pytrees, units, rotations, small linear algebra, result codes, the one Newton
driver, implicit differentiation, batching over devices, the persistent caches, progress bars and
the finite-difference gradient check. Imports nothing else of `mechanism`.
"""
