"""The fault campaign (issue 10, docs/faults.md): invariants checked over a recording
(:mod:`~ground.faults.invariants`, pure), real swarms started and faulted
(:mod:`~ground.faults.harness`), the cases (:mod:`~ground.faults.cases`) and the network
partition between two namespaces (:mod:`~ground.faults.netns`)."""
