"""`python -m guidance.bridge`: print the JSON Schema of the MQTT payloads."""

from guidance.bridge.schema import main

main()
