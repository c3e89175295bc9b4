"""Scores of the benchmark: versioned protocols, per-episode task scores, robust aggregates,
code-free submissions, evaluation backends, the results store and leaderboard reports.

=================  ==================================================================
module             contents
=================  ==================================================================
``protocol``       protocols as hashed data (``protocols/v1.json``, ``smoke.json``);
                   ``load_protocol(name)``
``scoring``        ``episode_score(task_name, metrics)``: a score in [0, 100] per task
``stats``          means of task means, IQM across runs, stratified-bootstrap
                   intervals, probability of improvement, Wilson intervals,
                   performance profiles (rliable's definitions)
``policy``         ONNX submissions with JSON sidecars, validated before use
``entries``        controller entries (``entries/*.json``), recipes (N >= 3 policies of
                   one recipe) and ``load_entry``
``private``        the private split: seeds from the keeper's secret (HMAC-SHA256),
                   a commitment on the card
``evaluate``       episodes in parallel processes or on Ray, bit-identical either way
``card``           score cards (format 2: the mean-of-task-means headline)
``recard``         ``python -m cheetah3_gym.scores.recard``: cards rewritten from their own episodes
``store``          the append-only SQLite store
``report``         terminal, Markdown and HTML leaderboards
``cli``            ``cheetah3 score`` and ``cheetah3 leaderboard``
``baselines``      ``python -m cheetah3_gym.scores.baselines``: every baseline card of a protocol
=================  ==================================================================

Nothing here imports ``training``: a submission is a file that runs no code.
"""
