cores: 2
printshellcmds: true
show-failed-logs: true
