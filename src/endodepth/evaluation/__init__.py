"""Evaluating a trained network (paper, "Experiment Setup").

:mod:`prediction` (depth of every test frame), :mod:`metrics` (depth errors and scalings),
:mod:`imlop` (bounded similarity registration), :mod:`ct` (one frame against the CT surface),
:mod:`fold` (a fold's SfM, dense-truth and CT evaluations and ``eval.csv``) and
:mod:`report` (tables and figures across folds).
"""
