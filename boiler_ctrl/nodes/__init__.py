"""The ROS 2 shell: one node per file, each with a ``main()`` and a console script, plus the
launcher, the discovery default and the DCS-side simulator for tests. Each callback is message -> core record -> pure function -> message. Imports ``core``,
``io`` and ``twin``; the only layer below the command line that imports rclpy.
"""
