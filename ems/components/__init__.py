"""Component models: plain functions over explicit, frozen parameter objects.

One module per physical component. Every function works on scalars and on
arrays (one operating point, a control grid or a whole cycle). Functions
marked as kernels are numba-compiled (``cache=True``) because the plant's
step function calls them; they are also callable from Python, so the same
code serves the simulator, the DP and the tests.
"""
