"""System identification of the cart-pole rig from recorded encoder counts and effort (no rclpy).

``excitation`` designs the bounded, track-safe input ``fdtsmc excite`` applies;
``bagdata`` reads a bag into uniform arrays; ``derivatives`` differentiates whole counts;
``model`` holds the linear-in-parameters form of core.plants.CartPole and the windowed
simulation of it; ``fit`` estimates the parameters; ``report`` prints and writes them.
"""
