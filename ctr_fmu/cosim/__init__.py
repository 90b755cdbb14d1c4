"""Co-simulation (FMI 2.0 and 3.0): the estimator, robot and environment units, their in-process
component face, the pythonfmu FMI 2 face (:mod:`ctr_fmu.cosim.fmu`), the pythonfmu3 FMI 3 face
(:mod:`ctr_fmu.cosim.fmu3`), the builder of both (:mod:`ctr_fmu.cosim.fmubuild`), the master, its
streamed run log (:mod:`ctr_fmu.cosim.runlog`) and fault injection (:mod:`ctr_fmu.cosim.injection`).

Importing this package loads neither fmpy nor pythonfmu nor pythonfmu3, so that the copy of it
shipped inside an FMU stays light inside the host's interpreter.
"""

from .components import Component, EnvironmentUnit, EstimatorUnit, RobotUnit, Unit
from .injection import Injection
from .master import CosimResult, Fault, Master
from .variables import Variable, VariableTable, environment_table, estimator_table, robot_table

__all__ = ["Component", "CosimResult", "EnvironmentUnit", "EstimatorUnit", "Fault", "Injection", "Master", "RobotUnit",
           "Unit", "Variable", "VariableTable", "environment_table", "estimator_table", "robot_table"]
