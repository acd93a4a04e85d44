"""The T1 motion core: the robot's kinematics read from rcsssmj's MJCF
(:mod:`.t1_model`), the server's physics offline (:mod:`.offline`), leg
inverse kinematics (:mod:`.ik`), the walking-pattern generator
(:mod:`.preview`, :mod:`.walk`), and its drivers in the offline model
(:mod:`.evaluate`) and on the live server (:mod:`.live`)."""
