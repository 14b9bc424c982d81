"""daor on ROS 2: the recogniser node (`daor ros node RUN`) and a simulated robot to run it
against (`daor ros sim`). Needs the ros extra: pip install "daor[ros]"."""
