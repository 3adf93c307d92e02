"""What is computed over designs and workspaces: the constant-orientation and stress-limited
workspace, section maps, load capacity, clearances and collisions of the parts, solid-model
export. Imports the layers below (core, the model, beams, compliant).
"""
