"""Fault injection (plant side): actuator faults (FSJF, LJF) and sensor fault channels (JPF, JVF)."""
