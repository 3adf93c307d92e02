"""The independent codes: the mechanism in OpenSees and CalculiX, one limb as a meshed solid in
CalculiX. Imports the layers below (core, the model, beams, compliant).
"""
