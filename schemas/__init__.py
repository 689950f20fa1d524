"""The shard contract: the only thing `superflow.pipeline` and `superflow.trainer` share."""
