"""PLC simulators: the chain twin served at a 10 ms task class over OPC UA or the UDP link.

:mod:`.twin_task` is the PLC's cyclic task on the twin with the fault knobs; :mod:`.opcua_server`
and :mod:`.udp_plc` serve its process image over the two protocols (``cascade plc-sim``).
"""
