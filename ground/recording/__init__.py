"""A run on disk: ``goalswap record`` and ``goalswap plot``.

Owns the recorder (:mod:`~ground.recording.record`: every key of a swarm into MCAP), the
payload-to-JSON conversion and schemas it writes (:mod:`~ground.recording.schemas`), reading
a recording back into arrays (:mod:`~ground.recording.reader`), turning it into the
simulator's result type so the same summary and figures apply
(:mod:`~ground.recording.field_run`), vehicle contacts as a run reports them
(:mod:`~ground.recording.contacts`) and the plot command (:mod:`~ground.recording.plot`).
"""
