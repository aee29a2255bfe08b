"""Shared hypothesis profile: a fixed derandomised profile keeps CI reproducible."""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "mount-env",
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("mount-env")
