"""The flags of a vertex's JND and the numbers of the two searches (:mod:`jnd.kernel` explains each).

They live here, in a module without numba, so that reading them (the profiler's results do) does not import
the compiled kernel; :mod:`jnd.kernel` compiles them in as constants and re-exports them.
"""

FLAG_AT_BOUND = 1
FLAG_JUMP = 2
FLAG_NO_PAIRS = 4
FLAG_MAX_EVALS = 8
FLAG_NON_MONOTONE = 16
FLAG_BEHIND_CAMERA = 32  # set by jnd.profiler: the vertex is behind the camera (not evaluated as visible)

METHOD_BISECTION = 0
METHOD_FIRST_CROSSING = 1
