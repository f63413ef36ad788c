import os

# As the CLI does: idle OpenMP threads wait passively, so torch is not slowed on shared cores.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
