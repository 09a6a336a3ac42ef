"""Frame codecs: pure functions between bytes (or library messages) and the boundary types.

One module per link: :mod:`controller.codecs.serial_codec` (MaxBotix ASCII and the
binary frame), :mod:`controller.codecs.can_codec` (the DBC, through cantools) and
:mod:`controller.codecs.mavlink_codec` (pymavlink messages). Each works both ways: the
controller side decodes sensor frames and encodes commands; the robot side (the HIL
bench, the tests) encodes sensor frames and decodes commands. A decoder raises only
:class:`~controller.errors.FrameError`; an encoder raises ``ValueError`` for a value its
frame cannot carry. Nothing here touches a port or a clock.
"""
