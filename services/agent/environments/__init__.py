"""Environments an episode runs in. Each names itself for what it is (see `Environment.name`)."""
