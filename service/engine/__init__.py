"""Run engine: ``engine.RunEngine`` (queue, worker, requests) over ``executor`` (one run), ``procedures``
(the sine step kinds and their checkpoints), ``streamed_steps`` (input patterns, streamed references;
``command_player`` times their voltage commands), ``step_kinds`` (``procedure_for``), ``recorder`` (a
run's records), ``states`` (transitions and requests), ``ports`` (``RigPort``, ``Clock``), ``capture``,
``documents``, ``live``, ``can_log``."""
