# A cmor-hil campaign split over GitLab CI's `parallel:`: GitLab runs the share job N times
# with CI_NODE_INDEX = 1..N and CI_NODE_TOTAL = N, which are `--partition`'s K and N; the
# merge job joins the shares' campaign.json into the unsplit campaign's summary.
#
# Checked by harness/tests/campaign.rs, which runs each job's `script:` as GitLab would.
stages: [campaign, merge]

campaign-share:
  stage: campaign
  image: rust:latest
  parallel: 4
  script:
    - cargo build --release --locked -p cmor-harness --bin harness
    - export PATH="$PWD/target/release:$PATH"
    - harness campaign scenarios --partition "$CI_NODE_INDEX/$CI_NODE_TOTAL" --out "share-$CI_NODE_INDEX"
  artifacts:
    # Kept when runs failed: the merge lists them.
    when: always
    paths:
      - share-$CI_NODE_INDEX/campaign.json

campaign-merge:
  stage: merge
  image: rust:latest
  when: always
  needs:
    - job: campaign-share
      artifacts: true
  script:
    - cargo build --release --locked -p cmor-harness --bin harness
    - export PATH="$PWD/target/release:$PATH"
    - harness campaign merge share-*/campaign.json --out campaign
  artifacts:
    when: always
    paths:
      - campaign/
