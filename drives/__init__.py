"""Virtual hardware for stewart-hil: the rig's physical plant, CiA 402 drive emulators, rigs.

``drives`` may use ``stewart_hil``'s shared tables (units, CiA 402 words, config), never the
controller's model code (``stewart_hil.model``): a plant built on the controller's own equations
would hide the controller's modelling errors.
"""
