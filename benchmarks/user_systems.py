"""User systems for the benchmarks: not from the paper (`benchmarks/growth.py --systems
benchmarks/user_systems.py:cubic_obstacle`)."""
import sympy as sp

from safedoa import System

x, y = sp.symbols("x y")

# a damped linear map with a cubic term (the DOA is bounded: large |x| diverges) and one
# round obstacle of radius 0.2 at (1, 0)
mine = System(name="mine", states=[x, y], f=[0.9 * x + 0.1 * y, -0.1 * x + 0.8 * y + 0.05 * x**3],
              domain=[(-2, 2), (-2, 2)], g=[1 + 0.04 - ((x - 1) ** 2 + y**2)], dt=0.1,
              description="user map: damped linear + cubic, obstacle at (1, 0), radius 0.2")
