"""Sequences: one keyframe at a time, with state carried by the server (issue 11).

``engine``      the table of live sequences, their steps, idle timeout and cap
``steps``       a step's answer, the sequence id, the compacted state
``tokens``      the signed, portable state token
``parameters``  Triton's sequence parameters of a v2 request (REST and gRPC)

The engine drives each version's predictor (``service.predictors``) through
its family-agnostic ``prepare``/``run`` interface.
"""
