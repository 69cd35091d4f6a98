# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros <command>``."""

import sys

from cloudaae_ros.cli import main

if __name__ == '__main__':
    sys.exit(main())
