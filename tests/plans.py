"""Hand-made plans of the paper scenario shared by several test files."""

import numpy as np

# A collision-free plan of the paper scenario (seed 0 of the paper's GA) ...
FREE_GENES = np.array(
    [
        0.14248316117220705,
        2.641313931204012,
        -0.0006546219069853976,
        0.7914107120926825,
        0.705438505529929,
        0.6241574232916483,
        1.998915945978565,
        1.706638057284579,
        3.013973045327825,
    ]
)
# ... and the same plan with the via angle of joint 1 changed so that link 3
# sweeps through obstacle 1 (the paper's (-0.4, 1.5), r = 0.2) around t = 1.45-1.65 s.
COLLIDING_GENES = FREE_GENES.copy()
COLLIDING_GENES[0] = 0.75
