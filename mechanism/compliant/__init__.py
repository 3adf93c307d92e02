"""The compliant mechanism: the limbs as beam meshes, their condensation onto sliders and
platform, the forward / inverse / micro solves, masses and modes, macro-micro positioning, the
pseudo-rigid-body micro stage and the paper's linear stiffness model. Imports the layers below
(core, the model at the top level, beams).
"""
