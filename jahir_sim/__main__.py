"""`python -m jahir_sim` is the `jahir-sim` command."""

from __future__ import annotations

from jahir_sim.cli import main

raise SystemExit(main())
