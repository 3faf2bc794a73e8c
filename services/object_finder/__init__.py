"""object_finder: finds the support surface and catalogue objects in the depth camera's view.

OpenBLAS is limited to one thread before numpy loads: on the shared two-core machines its thread
pool spun on the plane fit's small products and made a request 2.5 × slower (0.53 → 0.21 s
profiled; docs/perception.md).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
