"""methods.paper"""
