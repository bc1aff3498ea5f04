"""Bus adapters around :class:`ppc_embedded.VehicleController`: CAN, MAVLink, and plants."""
