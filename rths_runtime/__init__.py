"""rths runtime: what runs in the lab at the loop rate.

Standard library only on the control path (``card``, ``rig``, ``dsp``,
``bundle``, ``loops``, ``log``); the simulated twin (``twin``) may use numpy.
It never imports ``rths_design``, scipy, control, cvxpy or matplotlib.
"""

__version__ = "0.1.0"
