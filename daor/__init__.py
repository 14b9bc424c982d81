"""daor: deep active object recognition by joint label and action prediction.

Importing the package registers the Gymnasium environments ``daor/ActiveRecognition-v0``
(recorded tracks) and ``daor/LiveRotation-v0`` (the simulator in closed loop), without
importing torch or pybullet: an environment's module loads when it is made.
"""

import gymnasium as _gym

__version__ = "0.1.0"
ENV_ID = "daor/ActiveRecognition-v0"
LIVE_ENV_ID = "daor/LiveRotation-v0"

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="daor.env.gym_env:ActiveRecognitionEnv")
if LIVE_ENV_ID not in _gym.registry:
    _gym.register(id=LIVE_ENV_ID, entry_point="daor.env.live:LiveRotationEnv")
