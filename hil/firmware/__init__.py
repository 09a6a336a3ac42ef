"""The firmware on the bench: the C step in the loop (SIL, ``--firmware host``), on an emulated Cortex-M4 (PIL),
and the oracles that hold it byte for byte equal to the Python controller."""
