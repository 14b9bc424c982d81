"""daor: deep active object recognition by joint label and action prediction.

Importing the package registers the Gymnasium environment ``daor/ActiveRecognition-v0``.
"""

from daor import env as env  # registers the Gymnasium environment

__version__ = "0.1.0"
