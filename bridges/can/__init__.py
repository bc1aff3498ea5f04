"""CAN bridge: the DBC codec, a controller node and a software plant on a python-can bus."""
