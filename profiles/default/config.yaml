cores: 2
printshellcmds: true
show-failed-logs: true
resources:
  - serial_port=1
