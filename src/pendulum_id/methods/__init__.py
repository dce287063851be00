"""The identification methods behind one interface (:class:`~pendulum_id.methods.base.Method`)
and the registry that routes data of each kind to them.

=============  ===========================  ===========================================
name           kinds                        what it does
=============  ===========================  ===========================================
``improved``   specific force               the equation of motion fitted around every
                                            turning point (:mod:`.eomfit`); the default
``paper``      specific force               the MMSJ 2016 paper's method (:mod:`.paper`)
``freeswing``  linear acceleration,         zero crossings and peaks of free-swing
               angular rate                 segments (:mod:`.freeswing`); the default
=============  ===========================  ===========================================

A new method subclasses :class:`~pendulum_id.methods.base.Method` and is registered here.
"""

from pendulum_id.methods.base import (
                                      KINDS,
                                      Method,
                                      Status,
                                      check_options,
                                      make_method,
                                      method_class,
                                      methods_for,
                                      register,
)
from pendulum_id.methods.eomfit.method import EomFitMethod
from pendulum_id.methods.freeswing.method import FreeSwingMethod
from pendulum_id.methods.paper.stream import PaperMethod

register(EomFitMethod, default_for=("specific_force",))
register(PaperMethod)
register(FreeSwingMethod, default_for=("linear_acceleration", "angular_rate"))

__all__ = ["KINDS", "EomFitMethod", "FreeSwingMethod", "Method", "PaperMethod", "Status",
           "check_options", "make_method", "method_class", "methods_for", "register"]
