"""The prosthesis as one unit (paper Fig. 2): sensors → force estimator → controller → motor."""
