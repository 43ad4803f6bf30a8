"""The rig process: plant, 1 kHz loop, controller, safety envelope and sample capture, in an OS process of its own.

The web server only asks (``link.RigLink``); the rig process (``worker.main``)
owns the hardware and decides. Nothing the server does (load, a stall, a crash)
can slow the loop: the loop shares no interpreter with the server, and it
stops the motor by itself when the server stops talking to it.
"""
