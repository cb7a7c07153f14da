"""Pieces shared by the vehicle and pavement models: parameter specs, the
project's exceptions and the time integrators (Zhai's explicit method, RK4).

Plain numpy, no FMI; both FMUs carry this package beside their model package.
"""
