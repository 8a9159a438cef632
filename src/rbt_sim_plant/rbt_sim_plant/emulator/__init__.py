"""The tester PLC emulator (ROS-free): the simulator core in real time behind the PLC's Modbus TCP
register map (``plc_emulator``), and the test bench's side door into it (``bench``)."""
