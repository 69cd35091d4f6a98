# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Command implementations behind ``python -m cloudaae_ros``."""
