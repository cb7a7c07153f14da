"""The one time limit of the suite's child processes.

It is a guard against a hung child (a deadlock, a host waiting forever),
never a measure of speed: no assertion may depend on how long anything
takes, so the suite passes on a loaded machine too. It is far above the
slowest child on a machine loaded several times over (the suite took 11
minutes under four busy loops on two cores, against 3 unloaded; its
slowest child, 20 standalone Pavement.fmu runs two at a time, about 2
minutes unloaded).
"""
#: seconds before a child process is taken for hung
HANG_TIMEOUT_S = 1800
