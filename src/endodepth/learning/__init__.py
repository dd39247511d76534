"""Learning depth from the sparse-form data (paper, "Network Architecture" and "Loss Design").

:mod:`model` (FC-DenseNet), :mod:`layers` (Depth Scaling, Flow from Depth, Depth Warping),
:mod:`losses` (Sparse Flow Loss, Depth Consistency Loss), the comparison methods'
:mod:`photometric` loss, :mod:`smoothness` and :mod:`pose_net`, :mod:`objectives` (what a
step minimises: the paper's or a baseline's), :mod:`pairs` (frame pairs and their loader),
:mod:`augmentation`, :mod:`device` (device and autocast choice, shared with prediction) and
:mod:`training` (the training loop).
"""
