"""The closed loop's parts as ROS 2 nodes on stock rclpy (docs/guide/ros2.md, docs/design.md
§11): message conversions (:mod:`.messages`), what every node shares (:mod:`.node`), the nodes
(:mod:`.mapper`, :mod:`.elevation`, :mod:`.planner`, :mod:`.follower`, :mod:`.sim`), the loop
over ROS 2 (:mod:`.navigate`) and the message packages PyPI lacks (:mod:`.interfaces`).
rclpy and the messages are imported inside the functions that use them: the ``ros2`` extra or
a sourced ROS 2 installation provides them."""
