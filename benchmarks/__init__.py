# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmarks, run by hand: ``python -m benchmarks.<name>``."""
