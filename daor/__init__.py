"""daor: deep active object recognition by joint label and action prediction.

Importing the package registers the Gymnasium environment ``daor/ActiveRecognition-v0``
(without importing torch: the environment's module loads when it is made).
"""

import gymnasium as _gym

__version__ = "0.1.0"
ENV_ID = "daor/ActiveRecognition-v0"

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="daor.env.gym_env:ActiveRecognitionEnv")
