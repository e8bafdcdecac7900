"""The companion service: the state estimate, the controllers (the learned-GP MPC), missions and
fences, pre-flight, the 25 Hz loop, requests from ground stations, whole flights.

    settings      FlightSettings, FlightSummary
    estimate      telemetry -> the paper's 8 quadrotor states (heading frame)
    missions      waypoints, fences, QGroundControl .plan files, mission items -> waypoints
    controllers   the Controller protocol: ExcitationPilot, WaypointController, HoldUntil
    status        what the autopilot last said (mode, armed, landed, home, STATUSTEXT)
    preflight     streams, EKF origin, telemetry rates, guided mode, arming, takeoff
    altitude      the climb-rate thrust that holds the altitude
    ground_station  DO_REPOSITION and mission uploads addressed to the companion
    service       Companion: the loop on vehicle time, recording, landing
    training      training tables from data files and flight logs; models from flight logs
    flight        one flight from connect to disarm: collect, fly (with --episodes re-learning)
"""
