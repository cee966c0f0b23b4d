"""User systems of our own, none from the paper, for tests/test_user_systems.py (and
`safedoa ... tests/user_systems.py:NAME` from the command line)."""
import sympy as sp

from safedoa import System

x, y, z = sp.symbols("x y z")
r2 = x**2 + y**2
c, s = sp.cos(sp.Rational(1, 2)), sp.sin(sp.Rational(1, 2))
# a map with no time step: |f(x)| = |x| (1 + |x|^2) / 2, turned by 0.5 rad; safe DOA the unit disc minus an obstacle's shadow
fast = System(name="fast_map", states=[x, y], f=[(1 + r2) / 2 * (c * x - s * y), (1 + r2) / 2 * (s * x + c * y)],
              domain=[(-1.5, 1.5)] * 2, g=[1 + sp.Rational(3, 20) - ((x - sp.Rational(1, 2))**2 + (y - sp.Rational(3, 10))**2) / sp.Rational(3, 20)])
# a slowly sampled softening Duffing oscillator (saddles at x = +-1), Euler step 0.02
dt = sp.Rational(1, 50)
slow = System(name="slow_duffing", states=[x, y], f=[x + dt * y, y + dt * (-x - y / 2 + x**3)],
              domain=[(-2, 2)] * 2, g=[1 + sp.Rational(1, 10) - ((x - sp.Rational(2, 5))**2 + (y - sp.Rational(2, 5))**2) / sp.Rational(1, 10)], dt=0.02)
# a 3-D map: each coordinate (x + x^3) / 2, coupled by a small rotation in (x, y); a ball obstacle
three = System(name="three_map", states=[x, y, z],
               f=[(x + x**3) / 2 + y / 10, (y + y**3) / 2 - x / 10, (z + z**3) / 2],
               domain=[(-1.5, 1.5)] * 3, g=[1 + sp.Rational(1, 5) - ((x - sp.Rational(1, 2))**2 + y**2 + (z - sp.Rational(1, 2))**2) / sp.Rational(1, 5)])
# a 3-D flow, Euler step 0.05: each coordinate x' = -x + x^3 (unstable equilibria at +-1),
# turned slowly in (x, y); a ball obstacle
h = sp.Rational(1, 20)
flow3 = System(name="flow_3d", states=[x, y, z],
               f=[x + h * (-x + x**3 + y / 2), y + h * (-y + y**3 - x / 2), z + h * (-z + z**3)],
               domain=[(-1.5, 1.5)] * 3, g=[1 + sp.Rational(1, 10) - ((x - sp.Rational(1, 2))**2 + y**2 + (z + sp.Rational(1, 2))**2) / sp.Rational(1, 10)],
               dt=h)
# a 2-D polynomial map, a damped rotation whose cubic term makes the DOA bounded (large |y|
# diverges); one round obstacle of radius 1/4 at (0.8, -0.6)
poly = System(name="poly_map", states=[x, y],
              f=[sp.Rational(4, 5) * x - sp.Rational(3, 10) * y + x * y / 10,
                 sp.Rational(3, 10) * x + sp.Rational(7, 10) * y + sp.Rational(3, 20) * y**3],
              domain=[(-2, 2)] * 2,
              g=[1 + sp.Rational(1, 4) - ((x - sp.Rational(4, 5))**2 + (y + sp.Rational(3, 5))**2) / sp.Rational(1, 4)])
# a damped pendulum, Euler step 0.05, with two round obstacles of radius 0.3
k = sp.Rational(1, 20)
flow2 = System(name="pendulum_two_obstacles", states=[x, y],
               f=[x + k * y, y + k * (-sp.sin(x) - sp.Rational(2, 5) * y)],
               domain=[(-3, 3)] * 2, dt=k,
               g=[1 + sp.Rational(9, 100) - ((x - sp.Rational(6, 5))**2 + (y - sp.Rational(4, 5))**2),
                  1 + sp.Rational(9, 100) - ((x + 1)**2 + (y + sp.Rational(6, 5))**2)])
# two coupled softening Duffing oscillators, Euler step 0.05 (saddles where x1 or x3 = +-1),
# damped 0.5 and 0.6, coupled by a spring 1/5; a ball obstacle of radius 0.3 in 4-D; no
# Lyapunov candidate
x1, x2, x3, x4 = sp.symbols("x1 x2 x3 x4")
e = sp.Rational(1, 20)
duffing4 = System(name="coupled_duffing_4d", states=[x1, x2, x3, x4],
                  f=[x1 + e * x2, x2 + e * (-x1 + x1**3 - x2 / 2 + (x3 - x1) / 5),
                     x3 + e * x4, x4 + e * (-x3 + x3**3 - sp.Rational(3, 5) * x4 + (x1 - x3) / 5)],
                  domain=[(-1.6, 1.6)] * 4, dt=0.05,
                  g=[1 + sp.Rational(9, 100) - ((x1 - sp.Rational(3, 5))**2 + (x2 - sp.Rational(3, 10))**2
                                               + (x3 + sp.Rational(1, 2))**2 + (x4 - sp.Rational(1, 5))**2)])
