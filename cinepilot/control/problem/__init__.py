"""The MPC problem declared once.

- ``declare``: the vocabulary (parameter blocks, residuals, constraints, variable bounds).
- ``terms``, ``limits``, ``keepouts/``: the declarations (cost terms; the vehicle's and
  camera's limits; the keep-out family, one module per kind).
- ``definition``: the CineMPC problem as the list of those declarations.
- ``layout``, ``transcription``: what is derived from the list (parameter offsets, the
  NLP's rows, row kinds and bounds at a tick); the RTI's QP is derived in ``control.rti``.
"""
