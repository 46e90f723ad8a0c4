"""VDA 5050 digital twin: the simulated fleet speaks the interface real AGVs and fleet managers speak.

JSON messages over MQTT between a master control and each vehicle (topics ``order``, ``instantActions``,
``state``, ``visualization``, ``connection``, ``factsheet``), every one validated against the shipped JSON
schema of its version (``schemas/2.1.0``, ``schemas/3.0.0``; licence ``schemas/LICENSE.txt``).

- :mod:`.schema`     schema validation (a failing message is a :class:`~.schema.MessageError` naming topic,
                     field and vehicle);
- :mod:`.messages`   message builders, topics, timestamps and the 2.1.0 <-> 3.0.0 adapter;
- :mod:`.broker`     the Mosquitto child process (``--broker local``) and ``HOST:PORT`` parsing;
- :mod:`.transport`  the paho-mqtt clients (bounded connects, validated publish / receive, traffic log);
- :mod:`.vehicle`    one vehicle's order logic (accept / reject / update, node and action states, instant actions);
- :mod:`.twin`       the vehicle side: every AGV of the MuJoCo scene driven by its orders in real time;
- :mod:`.orders`     the master side's order building: a grid plan -> per-robot orders with a release horizon;
- :mod:`.master`     the master side: dispatching those orders and following the vehicles' states.
"""
