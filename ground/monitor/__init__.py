"""Watching a swarm live: ``goalswap monitor``.

Owns the passive zenoh observer (:mod:`~ground.monitor.watch`), the pure state that turns
decoded telemetry, truth, leader samples and events into one JSON-ready snapshot
(:mod:`~ground.monitor.state`), the event log lines (:mod:`~ground.monitor.text`), the rich
and plain renderers (:mod:`~ground.monitor.render`) and the command itself
(:mod:`~ground.monitor.cli`). ``goalswap up`` embeds the same watch and view.
"""
