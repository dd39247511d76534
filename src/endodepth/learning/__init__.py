"""Learning depth from the sparse-form data (paper, "Network Architecture" and "Loss Design").

:mod:`model` (FC-DenseNet), :mod:`layers` (Depth Scaling, Flow from Depth, Depth Warping),
:mod:`losses` (Sparse Flow Loss, Depth Consistency Loss), :mod:`pairs` (frame pairs and
their loader), :mod:`augmentation`, :mod:`device` (device and autocast choice, shared with
prediction) and :mod:`training` (the Siamese training loop).
"""
