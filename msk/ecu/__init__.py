"""What the ECUs run: the compiled low-level laws (:mod:`~msk.ecu.low_level`, :mod:`~msk.ecu.dsc_ecu`),
the gain/setpoint/measurement slot layout (:mod:`~msk.ecu.layout`), the gain set they are configured with
(:mod:`~msk.ecu.gainset`) and the Fig. B.1 state machine (:mod:`~msk.ecu.state`)."""
