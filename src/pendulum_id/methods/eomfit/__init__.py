"""methods.eomfit"""
