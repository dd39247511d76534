"""Self-supervised dense depth estimation for monocular endoscopy (Liu et al., IEEE TMI 2019)."""

__version__ = "0.1.0"
