import os

# Two XLA host devices, as snmap uses, so that the sharded paths are tested.
# Must be set before jax is imported anywhere.
_flag = "--xla_force_host_platform_device_count"
if _flag not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_flag}=2").strip()
