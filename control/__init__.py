"""Layer 2: what flies the flight model. Imports :mod:`sitl` only.

- :mod:`control.design`: the hover model from the linearisation, the LQR/LQG design
  (:func:`control.design.design`), the stand axes' designs;
- :mod:`control.kernels`: the compiled numeric core of one controller frame;
- :mod:`control.pilot`: the virtual pilot the scenarios fly with (:class:`control.pilot.VirtualPilot`);
- :mod:`control.stabiliser`: the onboard stabiliser behind the vehicle's flight modes;
- :mod:`control.stand`: the stand pilot of the identification sessions;
- :mod:`control.excitation`: the random-phase multisine (design and evaluation);
- :mod:`control.flightplan`: designed flights (a set-point tour and multisine offsets) and their pilot.

>>> from control.design import design, hover_model
>>> bool(design(hover_model()).summary()["max_closed_loop_pole_abs"] < 1.0)
True

The package itself imports nothing: import the module you need.
"""
