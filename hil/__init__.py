"""hybrid-hil: hybrid position/force control over CAN."""
__version__ = "0.1.0"
