"""A rig's queue: the rules once (``rules``), the board's queue in memory (``board.Turns``) and a rig agent's in
Redis (``agent.RigQueue``)."""
