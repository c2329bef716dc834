"""ROS 2 nodes; each module has a main() and a console_scripts entry (``ros2 run ikt_ros ...``).

``feature_extractor`` (sensor streams -> TrialFeatures), ``transfer_node`` (TrialFeatures ->
PropertyPrediction, ``predict_properties``) and ``bag_replay`` (a bag -> its topics + /clock).
They are node definitions (:class:`ikt_ros.runtime.NodeBase`): ``main()`` runs them with rclpy,
:class:`ikt_ros.runtime.OfflineHost` without ROS. Importing them never imports rclpy.
"""
