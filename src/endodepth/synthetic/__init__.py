"""The embedded synthetic endoscopy dataset: anatomy, texture, endoscope, trajectory, rendering.

`dataset.synthesize_subject` makes one subject (patient or cadaver); docs/synthetic.md describes
the files, units and conventions. Beside it, two small scenes with exact depth for the tests and
benchmarks: `cavity_scene` (a closed bumpy cavity, for IMLOP and the CT evaluation) and
`surface_scene` (a height field seen from above, for the training layers and losses).
"""
