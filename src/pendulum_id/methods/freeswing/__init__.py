"""methods.freeswing"""
