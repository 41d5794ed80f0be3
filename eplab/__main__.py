from eplab.cli import main

main()
