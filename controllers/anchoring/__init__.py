"""How the body does it: the anchoring backends, one module each (plus the MPC's model and
its cvxpy reference). Each backend module defines its class and its ``Options``; the
registry (:mod:`controllers.registry`) points at them."""
