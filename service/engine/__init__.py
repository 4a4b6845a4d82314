"""Run engine: ``engine.RunEngine`` (queue, worker, requests) over ``executor`` (one run), ``procedures``
(step kinds and their checkpoints), ``recorder`` (a run's records), ``states`` (transitions and
requests), ``ports`` (``RigPort``, ``Clock``), ``capture``, ``documents``, ``live``, ``can_log``."""
