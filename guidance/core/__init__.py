"""The paper, pure numpy: no I/O, no clock, no asyncio, no pydantic.

Modules, one concept each, named after the maths:
  params               the parameter set (spec section 4), frozen dataclasses
  scenario             what a mission becomes for the core: arrays and params
  light_transmission   free angle, distance factor, P(U_i)            eqs 1-7
  potential_fields     attraction, obstacle and inter-UAV repulsion    eqs 8-10
  escape               stall detection, weight boosting, E2/E3         Def. 2, Alg. 1
  avoidance_strategy   gap feasibility, incident angles, E1            Sit. 1-3, Alg. 2
  formation_law        u = u_alpha + u_beta + u_gamma; the methods     eq. 20, 32-33
  kinematics           n = H^-1 u, limits, Setpoint                    eqs 12-19
"""
