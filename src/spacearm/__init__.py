"""spacearm: free-floating space robots, singularity-robust planners and simulators.

After C. Zhou, M.-H. Jin, Y.-C. Liu, Z. Zhang, "Singularity robust path planning for real
time base attitude adjustment of free-floating space robot", IJAC 14(2), 2017. Where the
printed equations are wrong, the code follows the project's paper notes (docs/paper-notes.md),
cited by item as "notes E11".
"""

__version__ = "0.1.0"
