"""MAIL-Bench: the paired closed-loop protocol under mid-episode camera loss (paper §3).

Modules (import what you need; nothing heavy is imported here):
    faults      the nine cells and the auxiliary fault operators, composable schedules
    engine      one rollout: query plan, chunk discard at T_f, leakage-free delivery
    audit       the pre-onset prefix audit
    forks       prefix forks: fault rollouts start from the healthy rollout's state at T_f
    store       the SQLite results store (WAL, resumable, idempotent)
    execution   local process pool and Ray backends
    protocol    the run: healthy → T_healthy → nine fault rollouts, resume
    gym_wrapper camera faults for your own gymnasium eval loop
"""
