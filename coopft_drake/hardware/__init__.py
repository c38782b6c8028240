"""The LCM servo-board link: the same controller side, talking to a servo board over LCM.

- ``lcmtypes/`` (generated from the repository's ``lcmtypes/*.lcm``): the command and status messages.
- :mod:`.messages`: message <-> vector conversions (pure).
- :mod:`.link`: the link checks (missing, late, out-of-order, non-finite, foreign statuses; the board's
  admission of commands: pairing nonce, sequence, size, finite values; pure). docs/lcm_link.md.
- :mod:`.interface`: the controller side's hardware station (same port names as the simulated one).
- :mod:`.servo`: ``coopft servo``, the servo-board stand-in (the simulated station behind LCM) and its
  run loop; :mod:`.servo_systems` its command decoder and status sampler, :mod:`.servo_link` its end of
  the link (command admission, status publication, link-fault stop).
- :mod:`.run`: the controller side's run loop for ``hardware: true`` scenarios.
"""
