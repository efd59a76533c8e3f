"""System identification of the cart-pole rig from recorded encoder counts and effort (no rclpy).

``excitation`` designs the bounded, track-safe input ``fdtsmc excite`` applies;
``bagdata`` reads a bag into a Record; ``derivatives`` differentiates whole counts;
``model`` holds the linear-in-parameters form of core.plants.CartPole and the windowed
simulation of it; ``fit`` estimates the parameters; ``report`` prints and writes them;
``rehearse`` runs an excitation on a core RigCase without ROS (tests, accuracy table);
``accuracy`` measures recovery over family draws (docs/identification.md).
"""
