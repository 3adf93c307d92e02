"""A machine on its bench: manufacturing tolerances, measured poses, calibration and the
controller's corrected inverse kinematics (numpy and generated C). Imports the layers below
(core, the model, beams, compliant, analysis, verify).
"""
