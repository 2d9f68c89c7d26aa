"""spacearm: free-floating space robots, singularity-robust planners and simulators.

After C. Zhou, M.-H. Jin, Y.-C. Liu, Z. Zhang, "Singularity robust path planning for real
time base attitude adjustment of free-floating space robot", IJAC 14(2), 2017. Where the
printed equations are wrong, the code follows the project's ERRATA (cited by item number).
"""

__version__ = "0.1.0"
