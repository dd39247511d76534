"""The embedded synthetic endoscopy dataset: anatomy, texture, endoscope, trajectory, rendering.

`dataset.synthesize_subject` makes one subject (patient or cadaver); docs/synthetic.md describes
the files, units and conventions.
"""
