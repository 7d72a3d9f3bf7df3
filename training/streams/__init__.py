"""Continuous streams: recordings that run through several actions.

:mod:`training.streams.chained` makes them from single demos (seeded, ``cut`` or
``carried`` at the boundaries), :mod:`training.streams.segmentation` scores a
model's answers on them as the action-segmentation literature does, and
:mod:`training.streams.timeline` draws true segments against the answers.
"""
